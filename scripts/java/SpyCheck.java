// Checks what lcm-spy sees, with lcm-spy's own classes (lcm.jar) and the project's types jar on
// the class path.
//   java SpyCheck types FP_HEX...        -> one line per fingerprint: "<hex> <class name>" or "<hex> MISSING"
//   java SpyCheck screenshot OUT.png URL SECONDS
//                                        -> runs lcm-spy on URL (needs an X display, e.g. xvfb-run),
//                                           waits SECONDS, saves a screenshot of the screen to OUT.png
import java.awt.Rectangle;
import java.awt.Robot;
import java.awt.Toolkit;
import java.io.File;
import javax.imageio.ImageIO;

public class SpyCheck {
    public static void main(String[] args) throws Exception {
        if (args.length >= 1 && args[0].equals("types")) {
            lcm.spy.LCMTypeDatabase db = new lcm.spy.LCMTypeDatabase();
            for (int i = 1; i < args.length; i++) {
                long fp = Long.parseUnsignedLong(args[i], 16);
                Class<?> cls = db.getClassByFingerprint(fp);
                System.out.println(args[i] + " " + (cls == null ? "MISSING" : cls.getName()));
            }
            System.exit(0);
        } else if (args.length == 4 && args[0].equals("screenshot")) {
            lcm.spy.Spy.main(new String[] {"--lcm-url=" + args[2]});
            Thread.sleep((long) (Double.parseDouble(args[3]) * 1000));
            Rectangle screen = new Rectangle(Toolkit.getDefaultToolkit().getScreenSize());
            ImageIO.write(new Robot().createScreenCapture(screen), "png", new File(args[1]));
            System.exit(0);
        }
        System.err.println("usage: SpyCheck types FP_HEX... | SpyCheck screenshot OUT.png URL SECONDS");
        System.exit(2);
    }
}
